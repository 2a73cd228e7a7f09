"""The unicycle model against closed-form motion (circles, lines) and RK4."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trackplan.control.unicycle import body_velocity, rollout, step, step_rk4, wheel_speeds


def circle(t, v, omega, theta0=0.0):
    """Analytic pose at time t of a unicycle from (0, 0, theta0) with constant v, omega."""
    r = v / omega
    th = theta0 + omega * t
    return r * (math.sin(th) - math.sin(theta0)), -r * (math.cos(th) - math.cos(theta0)), th


@pytest.mark.parametrize("v, omega, theta0", [(1.0, 0.5, 0.0), (0.3, -2.0, 1.0),
                                              (2.0, 5.0, -2.5), (-0.7, 0.4, 0.2)])
def test_exact_arc_matches_analytic_circle(v, omega, theta0):
    pose = (0.0, 0.0, theta0)
    dt = 0.1
    for k in range(1, 101):
        pose = step(pose, v, omega, dt)
        np.testing.assert_allclose(pose, circle(k * dt, v, omega, theta0), atol=1e-11)


def test_straight_line_and_tiny_turn_rate():
    x, y, th = step((1.0, 2.0, 0.3), 2.0, 0.0, 0.5)
    np.testing.assert_allclose((x, y, th), (1 + math.cos(0.3), 2 + math.sin(0.3), 0.3),
                               atol=1e-15)
    # The series branch (|omega dt| tiny) agrees with the Taylor series of the circle
    # (x = t - w^2 t^3 / 6, y = w t^2 / 2 - w^3 t^4 / 24 at v = 1), to 1e-16 at t = 1.
    omega = 1e-5
    x, y, th = step((0.0, 0.0, 0.0), 1.0, omega, 1.0)
    assert x == pytest.approx(1 - omega**2 / 6, abs=1e-15)
    assert y == pytest.approx(omega / 2 - omega**3 / 24, rel=1e-12)
    assert th == pytest.approx(omega, rel=1e-15)


def test_rk4_converges_to_exact_arc_at_fourth_order():
    v, omega, T = 1.0, 1.5, 2.0

    def rk4_error(n):
        pose = (0.0, 0.0, 0.0)
        for _ in range(n):
            pose = step_rk4(pose, v, omega, T / n)
        return np.linalg.norm(np.subtract(pose[:2], circle(T, v, omega)[:2]))

    e1, e2 = rk4_error(20), rk4_error(40)
    assert e1 < 1e-5
    assert 12 < e1 / e2 < 20  # 2^4 = 16


def test_rollout_matches_repeated_steps():
    rng = np.random.default_rng(3)
    v = rng.uniform(0.1, 2.0, 200)
    omega = rng.uniform(-3.0, 3.0, 200)
    dt = rng.uniform(0.001, 0.05, 200)
    x, y, th = rollout((0.5, -1.0, 2.0), v, omega, dt)
    pose = (0.5, -1.0, 2.0)
    for i in range(200):
        pose = step(pose, v[i], omega[i], dt[i])
        np.testing.assert_allclose((x[i + 1], y[i + 1], th[i + 1]), pose, atol=1e-12)


def test_wheel_speeds_known_values():
    # straight: both wheels at v / r; spin in place: opposite wheels at omega b / (2 r)
    assert wheel_speeds(1.0, 0.0, 0.05, 0.4) == pytest.approx((20.0, 20.0))
    assert wheel_speeds(0.0, 2.0, 0.05, 0.4) == pytest.approx((-8.0, 8.0))


@settings(max_examples=50, deadline=None)
@given(st.floats(-3, 3), st.floats(-5, 5), st.floats(0.01, 0.5), st.floats(0.05, 1.0))
def test_wheel_speed_round_trip(v, omega, r, b):
    wl, wr = wheel_speeds(v, omega, r, b)
    v2, w2 = body_velocity(wl, wr, r, b)
    assert v2 == pytest.approx(v, abs=1e-9)
    assert w2 == pytest.approx(omega, abs=1e-9)
