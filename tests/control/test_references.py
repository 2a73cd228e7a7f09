"""The paper's references: Test 1's figure-eight against an independent ODE solve."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from trackplan.control.references import TEST1_PERIOD, builtin, paper_test1, paper_test2
from trackplan.planner.errors import InvalidInput


def paper_omega(t, a=1.218, b=11.446):
    """omega_r as printed in docs/paper.md, "The paper's simulation tests"."""
    return a * np.cos(0.24 * t) / (b * np.sin(0.24 * t) ** 2 + 1)


def solve_test1(t_eval, a, b):
    def f(t, s):
        return [math.cos(s[2]), math.sin(s[2]), paper_omega(t, a, b)]

    sol = solve_ivp(f, (0.0, t_eval[-1]), [0.0, 0.0, 0.0], t_eval=t_eval, method="DOP853",
                    rtol=1e-12, atol=1e-12)
    return sol.y


def test_period_and_sampling():
    ref = paper_test1()
    assert TEST1_PERIOD == pytest.approx(26.18, abs=0.005)
    assert ref.t[0] == 0.0 and ref.t[-1] == pytest.approx(TEST1_PERIOD, abs=1e-12)
    assert np.diff(ref.t).max() <= 0.01 + 1e-12
    np.testing.assert_allclose(ref.v, 1.0)
    np.testing.assert_allclose(ref.s, ref.t)
    np.testing.assert_allclose(ref.kappa, ref.omega)


def test_test1_closes_after_one_period():
    ref = paper_test1()
    end = np.array([ref.x[-1], ref.y[-1], ref.theta[-1]])
    np.testing.assert_allclose(end, [0.0, 0.0, 0.0], atol=1e-3)


def test_test1_matches_the_printed_turn_rate():
    ref = paper_test1()
    # the closed-form derivative and the printed constants agree to their 4 digits
    np.testing.assert_allclose(ref.omega, paper_omega(ref.t), atol=2e-4)
    # integrating the printed ODE independently lands within 3 mm (constant rounding)
    x, y, th = solve_test1(ref.t, 1.218, 11.446)
    assert np.abs(x - ref.x).max() < 3e-3
    assert np.abs(y - ref.y).max() < 3e-3
    assert np.abs(th - ref.theta).max() < 3e-4


def test_test1_quadrature_is_accurate():
    # with the exact constants of the closed form, an independent ODE solve agrees to 1e-9
    ref = paper_test1(duration=10.0, dt=0.05)
    x, y, th = solve_test1(ref.t, 1.5 * 3.383 * 0.24, 3.383**2)
    np.testing.assert_allclose(ref.x, x, atol=1e-9)
    np.testing.assert_allclose(ref.y, y, atol=1e-9)
    np.testing.assert_allclose(ref.theta, th, atol=1e-9)


def test_test1_size_as_the_paper_says():
    ref = paper_test1()
    assert np.ptp(ref.x) == pytest.approx(2.2, abs=0.05)
    assert np.ptp(ref.y) == pytest.approx(11.7, abs=0.05)
    # omega_r changes sign (docs/paper.md, note 1)
    assert ref.omega.min() < -1.0 < 1.0 < ref.omega.max()


def test_test1_duration_not_a_multiple_of_dt():
    ref = paper_test1(duration=1.005, dt=0.01)
    assert ref.t[-1] == pytest.approx(1.005) and ref.t[-2] == pytest.approx(1.0)


def test_builtin_names():
    assert builtin("paper_test1").duration == pytest.approx(60.0)  # the Test 1 run
    assert builtin("paper_test1", duration=100.0).duration == pytest.approx(100.0)
    assert builtin("paper_test1", duration=60.0).duration == pytest.approx(60.0)
    assert builtin("paper_test1", duration=5.0).duration == pytest.approx(TEST1_PERIOD)
    with pytest.raises(InvalidInput, match="reference must be one of") as info:
        builtin("figure8")
    assert info.value.field == "reference"


@pytest.mark.parametrize("kwargs, field", [(dict(dt=0.0), "dt"),
                                           (dict(duration=float("inf")), "duration")])
def test_test1_validation(kwargs, field):
    with pytest.raises(InvalidInput) as info:
        paper_test1(**kwargs)
    assert info.value.field == field


def test_test2_is_the_planned_n_shape():
    ref = paper_test2()
    # Section II-D limits: v in [0.1, 3] m/s, omega_max = pi/4
    assert ref.v.min() >= 0.1 * (1 - 1e-9) and ref.v.max() <= 3.0 * (1 + 1e-9)
    assert np.abs(ref.omega).max() <= math.pi / 4 * (1 + 1e-9)
    # from the lower-left start (1, 1) to the upper-right goal (7, 7)
    np.testing.assert_allclose([ref.x[0], ref.y[0]], [1.0, 1.0], atol=0.05)
    np.testing.assert_allclose([ref.x[-1], ref.y[-1]], [7.0, 7.0], atol=0.05)
