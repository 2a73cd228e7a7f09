"""The Trajectory type, time sampling, and the open-loop replay oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trackplan.planner.errors import InvalidInput
from trackplan.planner.trajectory import (
    MAX_SAMPLES,
    Trajectory,
    arc_chords,
    arc_positions,
    open_loop_replay,
    replay_errors,
    sample_times,
)


def circle(radius: float = 2.0, v: float = 0.5, dt: float = 0.05, turns: float = 1.0):
    """Exact samples of a counter-clockwise circle driven at constant speed."""
    t = np.arange(0.0, 2 * math.pi * radius * turns / v, dt)
    theta = v / radius * t
    return Trajectory(t=t, x=radius * np.sin(theta), y=radius * (1 - np.cos(theta)),
                      theta=theta, v=np.full_like(t, v), omega=np.full_like(t, v / radius),
                      kappa=np.full_like(t, 1 / radius), s=v * t)


def test_sample_times_spacing_and_end():
    t = sample_times(1.0, 0.3)
    np.testing.assert_allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0], atol=1e-12)
    t = sample_times(0.9, 0.3)  # the end coincides with a regular sample: no duplicate
    np.testing.assert_allclose(t, [0.0, 0.3, 0.6, 0.9], atol=1e-12)
    assert np.all(np.diff(t) > 0)


@pytest.mark.parametrize("dt", [0.0, -1.0, math.nan, math.inf])
def test_sample_times_rejects_bad_dt(dt):
    with pytest.raises(InvalidInput, match="options.sample_dt"):
        sample_times(1.0, dt)


@pytest.mark.parametrize("dt", [1e-310, 1e-7])
def test_sample_times_bounds_the_count(dt):
    with pytest.raises(InvalidInput, match=f"at most {MAX_SAMPLES}"):
        sample_times(100.0, dt)


def test_arc_positions_constant_acceleration():
    # from rest at a = 2 m/s^2 for 1 s, then constant 2 m/s for 1 s
    t_nodes = np.array([0.0, 1.0, 2.0])
    s_nodes = np.array([0.0, 1.0, 3.0])
    v_nodes = np.array([0.0, 2.0, 2.0])
    a = np.array([2.0, 0.0])
    s, v = arc_positions(t_nodes, s_nodes, v_nodes, a, np.array([0.0, 0.5, 1.0, 1.5, 2.0]))
    np.testing.assert_allclose(s, [0.0, 0.25, 1.0, 2.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(v, [0.0, 1.0, 2.0, 2.0, 2.0], atol=1e-12)


def test_open_loop_replay_of_an_exact_circle_is_exact():
    traj = circle()
    theta_err, pos_err = replay_errors(traj)
    assert theta_err < 1e-12
    assert pos_err < 1e-9


def test_replay_detects_an_inconsistent_trajectory():
    traj = circle()
    wrong = Trajectory(t=traj.t, x=traj.x, y=traj.y, theta=traj.theta, v=traj.v * 1.1,
                       omega=traj.omega, kappa=traj.kappa, s=traj.s)
    x, y, _ = open_loop_replay(wrong)
    assert np.max(np.hypot(x - traj.x, y - traj.y)) > 0.1


def test_trajectory_validation_names_the_field():
    base = circle()
    fields = {name: getattr(base, name) for name in ("t", "x", "y", "theta", "v", "omega",
                                                      "kappa", "s")}
    with pytest.raises(InvalidInput, match="trajectory.v has 3 samples"):
        Trajectory(**{**fields, "v": np.ones(3)})
    bad_t = fields["t"].copy()
    bad_t[5] = bad_t[4]
    with pytest.raises(InvalidInput, match="trajectory sample 5"):
        Trajectory(**{**fields, "t": bad_t})
    nan_x = fields["x"].copy()
    nan_x[2] = math.nan
    with pytest.raises(InvalidInput, match="trajectory.x contains a non-finite"):
        Trajectory(**{**fields, "x": nan_x})
    with pytest.raises(InvalidInput, match="at least 2 samples"):
        Trajectory(**{k: v[:1] for k, v in fields.items()})
    assert base.duration == pytest.approx(base.t[-1])
    assert len(base) == base.t.size
    with pytest.raises(ValueError):
        base.x[0] = 1.0  # arrays are read-only


def test_arc_chords_of_known_arcs():
    # A quarter circle of radius 2 from heading 0 ends at (2, 2); a half circle at (0, 4);
    # a straight segment is its own chord; a left quarter turn from heading pi/2 ends at
    # (-2, 2).
    r = 2.0
    dx, dy = arc_chords(np.array([0.0, 0.0, 0.0, math.pi / 2]),
                        np.array([math.pi / 2, math.pi, 0.0, math.pi / 2]),
                        np.array([math.pi * r / 2, math.pi * r, 1.5, math.pi * r / 2]))
    np.testing.assert_allclose(dx, [r, 0.0, 1.5, -r], atol=1e-12)
    np.testing.assert_allclose(dy, [r, 2 * r, 0.0, r], atol=1e-12)
