"""The spatial velocity assignment (docs/paper.md, step 5, notes 1-3) against its defining rules."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from trackplan.planner.errors import CurvatureInfeasible, InvalidInput
from trackplan.planner.velocity import spatial_velocities, speed_limits

V_MIN, V_MAX, OMEGA_MAX = 0.1, 3.0, math.pi / 4  # the paper's Section II-D limits


def test_low_curvature_drives_v_max_with_omega_kappa_v_max():
    kappa = np.array([0.0, 0.05, -0.1, OMEGA_MAX / V_MAX])
    v, omega = spatial_velocities(kappa, V_MIN, V_MAX, OMEGA_MAX)
    assert_allclose(v, V_MAX, rtol=0, atol=0)
    # Note 3: omega = kappa * v_max, not kappa_min * v_max (= omega_max).
    assert_allclose(omega, kappa * V_MAX, rtol=1e-15)
    assert abs(omega[1]) < OMEGA_MAX


def test_high_curvature_saturates_omega_with_sign():
    kappa = np.array([0.5, -0.5, 2.0, -2.0 * math.pi])
    v, omega = spatial_velocities(kappa, V_MIN, V_MAX, OMEGA_MAX)
    assert_allclose(v, OMEGA_MAX / np.abs(kappa), rtol=1e-15)
    assert_allclose(omega, np.sign(kappa) * OMEGA_MAX, rtol=1e-15)


def test_kappa_max_by_eq_2_not_the_papers_half_pi():
    # Note 2: kappa_max = omega_max / v_min = 2.5 pi, not 0.5 pi.
    kappa_max = OMEGA_MAX / V_MIN
    assert_allclose(kappa_max, 2.5 * math.pi, rtol=1e-15)
    v, omega = spatial_velocities(np.array([kappa_max, -kappa_max, 0.5 * math.pi + 0.1]),
                                  V_MIN, V_MAX, OMEGA_MAX)
    assert_allclose(v[:2], V_MIN, rtol=1e-12)
    assert_allclose(omega[:2], [OMEGA_MAX, -OMEGA_MAX], rtol=1e-12)


def test_speed_is_continuous_across_kappa_min():
    kappa_min = OMEGA_MAX / V_MAX
    eps = 1e-9
    u = speed_limits(np.array([kappa_min - eps, kappa_min + eps]), V_MIN, V_MAX, OMEGA_MAX)
    assert abs(u[1] - u[0]) < 1e-7


def test_curvature_above_kappa_max_names_where():
    s = np.array([0.0, 1.0, 2.5, 3.0])
    kappa = np.array([0.0, 1.0, -9.0, 0.0])  # 9 > 2.5 pi = 7.85
    with pytest.raises(CurvatureInfeasible, match=r"s = 2\.5000 m") as err:
        spatial_velocities(kappa, V_MIN, V_MAX, OMEGA_MAX, s=s)
    assert "kappa_max" in str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"v_min": 0.0}, "robot.v_min"),
        ({"v_max": 0.05}, "robot.v_max"),
        ({"omega_max": -1.0}, "robot.omega_max"),
        ({"v_max": float("nan")}, "robot.v_max"),
    ],
)
def test_bad_limits_name_the_field(kwargs, field):
    limits = {"v_min": V_MIN, "v_max": V_MAX, "omega_max": OMEGA_MAX, **kwargs}
    with pytest.raises(InvalidInput, match=field.replace(".", r"\.")) as err:
        speed_limits(np.zeros(3), **limits)
    assert err.value.field == field


@settings(max_examples=60, deadline=None)
@given(
    kappa=st.lists(st.floats(-7.8, 7.8, allow_nan=False), min_size=1, max_size=40),
    v_min=st.floats(0.05, 0.5),
    span=st.floats(1.0, 10.0),
    omega_max=st.floats(0.2, 5.0),
)
def test_assignment_respects_the_limits(kappa, v_min, span, omega_max):
    v_max = v_min * span
    kappa = np.clip(np.array(kappa), -omega_max / v_min, omega_max / v_min)
    v, omega = spatial_velocities(kappa, v_min, v_max, omega_max)
    assert np.all(v >= v_min * (1 - 1e-12))
    assert np.all(v <= v_max)
    assert np.all(np.abs(omega) <= omega_max * (1 + 1e-12))
    assert_allclose(omega, kappa * v, rtol=1e-15)  # eq. 1
    # The fastest speed the two limits allow: v_max or omega_max / |kappa|.
    with np.errstate(divide="ignore", over="ignore"):
        oracle = np.minimum(v_max, omega_max / np.abs(kappa))
    assert_allclose(v, np.maximum(oracle, v_min), rtol=1e-12)
