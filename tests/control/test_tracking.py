"""Error (10), law (11), saturation and the gain check (docs/paper.md, note 8)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trackplan.control.references import paper_test1
from trackplan.control.tracking import (
    Gains,
    SimRobot,
    control_law,
    gains_within_limits,
    law_scalar,
    saturate,
    saturate_scalar,
    tracking_error,
)
from trackplan.control.unicycle import wheel_speeds
from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import Trajectory

finite = st.floats(-10, 10)
TEST1_ROBOT = SimRobot(v_min=0.5, v_max=1.5, omega_max=5.0)


def test_tracking_error_in_robot_frame():
    # Robot at the origin facing +y: a reference 1 m ahead is x_e = 1, 1 m to its left y_e = 1.
    assert tracking_error((0, 0, math.pi / 2), (0, 1, math.pi / 2)) == pytest.approx((1, 0, 0))
    assert tracking_error((0, 0, math.pi / 2), (-1, 0, 0.0)) == pytest.approx(
        (0, 1, -math.pi / 2))
    # heading error is not wrapped (docs/paper.md, note 9)
    assert tracking_error((0, 0, 0.0), (0, 0, 3 * math.pi))[2] == pytest.approx(3 * math.pi)


@settings(max_examples=60, deadline=None)
@given(finite, finite, finite, finite, finite, finite)
def test_tracking_error_preserves_distance(x, y, th, xr, yr, thr):
    x_e, y_e, th_e = tracking_error((x, y, th), (xr, yr, thr))
    assert math.hypot(x_e, y_e) == pytest.approx(math.hypot(xr - x, yr - y), abs=1e-9)
    assert th_e == pytest.approx(thr - th)


def test_law_at_zero_error_is_the_reference():
    v, w = control_law(0.0, 0.0, 0.0, 0.8, -0.3, Gains())
    assert (float(v), float(w)) == pytest.approx((0.8, -0.3))


def test_law_known_value():
    # x_e = 1, y_e = 0, theta_e = pi: S = sqrt 2, sin(pi/2) = 1, cos(pi/2) = 0
    v, w = control_law(1.0, 0.0, math.pi, 1.0, 0.2, Gains(c1=0.5, c2=10.0, c3=5.0))
    assert float(v) == pytest.approx(1.0 + 0.5 / math.sqrt(2))
    assert float(w) == pytest.approx(0.2 - 10.0 / math.sqrt(2) + 5.0)


def test_law_depends_on_unwrapped_heading():
    # theta_e and theta_e + 2 pi give opposite sin(theta_e / 2): the law turns the other way.
    _, w1 = control_law(0.0, 0.0, 0.5, 1.0, 0.0, Gains())
    _, w2 = control_law(0.0, 0.0, 0.5 + 2 * math.pi, 1.0, 0.0, Gains())
    assert float(w1) > 0 > float(w2)


@settings(max_examples=80, deadline=None)
@given(finite, finite, st.floats(-20, 20), st.floats(0, 3), st.floats(-3, 3),
       st.floats(0.01, 5), st.floats(0.01, 20), st.floats(0.01, 10))
def test_law_bounds_of_note_8(x_e, y_e, th_e, v_r, w_r, c1, c2, c3):
    g = Gains(c1, c2, c3)
    v, w = control_law(x_e, y_e, th_e, v_r, w_r, g)
    assert abs(float(v) - v_r) <= c1 + 1e-12
    assert abs(float(w)) <= abs(w_r) + c2 * v_r + c3 + 1e-9


@settings(max_examples=80, deadline=None)
@given(finite, finite, finite, finite, finite, st.floats(-20, 20), st.floats(0, 3),
       st.floats(-3, 3))
def test_scalar_law_matches_vectorised(x, y, th, xr, yr, thr, v_r, w_r):
    g = Gains()
    v, w = control_law(*tracking_error((x, y, th), (xr, yr, thr)), v_r, w_r, g)
    v2, w2 = law_scalar(x, y, th, xr, yr, thr, v_r, w_r, g.c1, g.c2, g.c3)
    assert v2 == pytest.approx(float(v), abs=1e-12)
    assert w2 == pytest.approx(float(w), abs=1e-12)


def test_saturate_clips_and_reports():
    r = TEST1_ROBOT
    assert saturate(1.0, 1.0, r, 1.0) == (1.0, 1.0, False)
    assert saturate(2.0, -7.0, r, 1.0) == (1.5, -5.0, True)
    assert saturate(0.1, 0.0, r, 1.0) == (0.5, 0.0, True)
    # on a ramp (v_r < v_min) the lower bound follows v_r
    assert saturate(0.1, 0.0, r, 0.2) == (0.2, 0.0, True)
    assert saturate(0.3, 0.0, r, 0.2) == (0.3, 0.0, False)


def test_saturate_wheel_limit_keeps_curvature():
    r = SimRobot(v_min=0.1, v_max=2.0, omega_max=10.0, wheel_radius=0.05, track_width=0.4,
                 wheel_speed_max=20.0)  # 1 m/s per wheel
    v, w, sat = saturate(1.0, 2.0, r, 1.0)  # wheels 0.8 and 1.2 m/s
    assert sat
    assert w / v == pytest.approx(2.0)
    assert max(np.abs(wheel_speeds(v, w, 0.05, 0.4))) == pytest.approx(20.0)
    # spinning hard at low speed: curvature scaling would drop v below v_min, so v stays at
    # v_min and |omega| shrinks until the fast wheel is at its limit
    v, w, sat = saturate(0.1, 10.0, r, 1.0)
    assert v == pytest.approx(0.1)
    assert 0.1 + w * 0.2 == pytest.approx(1.0)


@settings(max_examples=150, deadline=None)
@given(st.floats(-5, 5), st.floats(-20, 20), st.floats(0, 3),
       st.sampled_from([None, 15.0, 40.0]))
def test_saturate_stays_within_limits_and_matches_scalar(v, w, v_r, wheel_max):
    r = SimRobot(v_min=0.2, v_max=2.0, omega_max=3.0, wheel_radius=0.05, track_width=0.3,
                 wheel_speed_max=wheel_max)
    vs, ws, sat = saturate(v, w, r, v_r)
    lo = min(0.2, v_r)
    assert lo - 1e-12 <= vs <= 2.0 + 1e-12
    assert abs(ws) <= 3.0 + 1e-12
    if wheel_max is not None:
        assert max(np.abs(wheel_speeds(vs, ws, 0.05, 0.3))) <= wheel_max * (1 + 1e-12)
    lin = math.inf if wheel_max is None else 0.05 * wheel_max
    v2, w2, sat2 = saturate_scalar(v, w, lo, 2.0, 3.0, 0.15, lin)
    assert (v2, w2, sat2) == (pytest.approx(vs, abs=1e-12), pytest.approx(ws, abs=1e-12), sat)
    assert sat == (abs(vs - v) > 1e-12 or abs(ws - w) > 1e-12)


def test_saturate_vectorised():
    vs, ws, sat = saturate(np.array([0.0, 1.0, 3.0]), np.array([0.0, 6.0, 1.0]), TEST1_ROBOT,
                           np.array([1.0, 1.0, 0.3]))
    np.testing.assert_allclose(vs, [0.5, 1.0, 1.5])
    np.testing.assert_allclose(ws, [0.0, 5.0, 1.0])
    assert sat.tolist() == [True, True, True]


def test_gain_check_on_test1_reports_omega_bound():
    ok, msg = gains_within_limits(paper_test1(), Gains(0.5, 10.0, 5.0), TEST1_ROBOT)
    # max |omega_r| = 1.5 * 3.383 * 0.24 = 1.21788 at t = 0; + c2 v_r + c3 = 16.22 (note 8)
    assert not ok
    assert "16.22 rad/s > omega_max = 5" in msg
    assert "v_max" not in msg  # v_r + c1 = 1.5 = v_max is within the limit


def test_gain_check_passes_small_gains():
    ok, msg = gains_within_limits(paper_test1(), Gains(0.3, 1.0, 1.0), TEST1_ROBOT)
    assert ok, msg
    # v_r - c1 < v_min is reported
    ok, msg = gains_within_limits(paper_test1(), Gains(0.6, 1.0, 1.0), TEST1_ROBOT)
    assert not ok and "v_r - c1 falls to 0.4" in msg and "v_max" in msg


def test_gain_check_wheel_limit():
    t = np.linspace(0, 1, 5)
    ref = Trajectory(t=t, x=t, y=0 * t, theta=0 * t, v=np.ones(5), omega=0 * t,
                     kappa=0 * t, s=t)
    robot = SimRobot(0.1, 2.0, 10.0, wheel_radius=0.05, track_width=0.4, wheel_speed_max=30.0)
    ok, msg = gains_within_limits(ref, Gains(0.5, 1.0, 1.0), robot)
    # (1.5 + (0 + 1 + 1) * 0.2) / 0.05 = 38 rad/s > 30
    assert not ok and "38 rad/s > wheel_speed_max" in msg


@pytest.mark.parametrize("kwargs, field", [
    (dict(c1=0.0), "controller.c1"), (dict(c2=-1.0), "controller.c2"),
    (dict(c3=float("nan")), "controller.c3"),
])
def test_gains_validation_names_the_field(kwargs, field):
    with pytest.raises(InvalidInput, match=field) as info:
        Gains(**kwargs)
    assert info.value.field == field


@pytest.mark.parametrize("kwargs, field", [
    (dict(v_min=-0.1, v_max=1.0, omega_max=1.0), "robot.v_min"),
    (dict(v_min=1.0, v_max=0.5, omega_max=1.0), "robot.v_max"),
    (dict(v_min=0.1, v_max=1.0, omega_max=0.0), "robot.omega_max"),
    (dict(v_min=0.1, v_max=1.0, omega_max=1.0, wheel_radius=-1.0), "robot.wheel_radius"),
    (dict(v_min=0.1, v_max=1.0, omega_max=1.0, wheel_speed_max=5.0), "robot.wheel_speed_max"),
    (dict(v_min=0.5, v_max=1.0, omega_max=1.0, wheel_radius=0.05, track_width=0.3,
          wheel_speed_max=5.0), "robot.wheel_speed_max"),
])
def test_robot_validation_names_the_field(kwargs, field):
    with pytest.raises(InvalidInput, match=field) as info:
        SimRobot(**kwargs)
    assert info.value.field == field
